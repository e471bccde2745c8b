"""The book's machinery: chapter execution (:mod:`~imututorial.booktools.execute`), the
embedded rerun viewer (:mod:`~imututorial.booktools.viewer`), page hooks
(:mod:`~imututorial.booktools.pages`), the method chapters' population section
(:mod:`~imututorial.booktools.population`) and the all-methods chapter's cost table
(:mod:`~imututorial.booktools.speed`)."""

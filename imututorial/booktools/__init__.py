"""The book's machinery: chapter execution (:mod:`~imututorial.booktools.execute`), the
embedded rerun viewer (:mod:`~imututorial.booktools.viewer`) and page hooks
(:mod:`~imututorial.booktools.pages`)."""

# Jupyter Book 1.x configuration (built from the repository root: `jupyter-book build .`)
title: "imututorial: inertial upper-limb motion tracking"
author: the imututorial developers
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns:
  - .venv
  - _build
  - data
  - tests
  - imututorial
  - .ci
  - README.md
  - book/_generated
  - "**/.ipynb_checkpoints"
  - .pytest_cache
  - .ruff_cache
  - .git
  - benchmarks

execute:
  # Every chapter runs at every build: every number in the book is computed here.
  execute_notebooks: force
  timeout: 900
  allow_errors: false
  # Chapters write their rerun recordings and tables below book/_generated (git-ignored).
  run_in_temp: false

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution

bibtex_bibfiles:
  - book/references.bib

# The one URL of the repository: it drives the repository button and the launch buttons
# (Binder, Colab), which stay hidden while it is empty (imututorial.booktools.reader).
repository:
  url: ""
  branch: main

html:
  use_issues_button: false
  # switched on by imututorial.booktools.reader when repository.url is set (Jupyter Book
  # refuses it without a URL)
  use_repository_button: false
  use_edit_page_button: false
  # .md source, .pdf (print) and the chapter as a .ipynb (written at build with jupytext)
  use_download_button: true
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: "Every number in this book is computed when the book is built."

launch_buttons:
  notebook_interface: classic
  binderhub_url: "https://mybinder.org"
  colab_url: "https://colab.research.google.com"
  thebe: false

latex:
  latex_documents:
    targetname: imututorial.tex

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
    # The API reference (book/api.md): pages generated from the numpydoc docstrings.
    - sphinx.ext.autodoc
    - sphinx.ext.autosummary
    - sphinx.ext.napoleon
    # rerun's web viewer, taken from the rerun-sdk at build time, published as _rerun/.
    - imututorial.booktools.viewer
    # Pages load without console errors (duplicate thebe script, empty theme mode).
    - imututorial.booktools.pages
    # Each chapter as a .ipynb download, the repository and launch buttons from one URL,
    # the palette of the plots in every page.
    - imututorial.booktools.reader
    # With IMUTUTORIAL_BOOK_EXECUTED set (make book, make test): the chapters executed in
    # parallel just before by `python -m imututorial.booktools.execute`; without it, force.
    - imututorial.booktools.execute
  config:
    # Figures, tables and equations numbered (per chapter: html.use_multitoc_numbering).
    numfig: true
    # autosummary writes one page per module into book/_api (git-ignored) at every build.
    autosummary_generate: true
    templates_path:
      - book/_templates
    autodoc_member_order: bysource
    napoleon_google_docstring: false
    napoleon_numpy_docstring: true
    # Parameter and return types stay text ("(n, 3) array, mm"), not cross-references.
    napoleon_use_param: false
    napoleon_use_rtype: false
    # Nitpicky (-n) builds resolve every type in a signature. There is no intersphinx
    # offline, so types of other packages cannot resolve: ignore exactly those.
    nitpick_ignore_regex:
      - ["py:(class|obj|exc|func|meth|data|mod|attr)", "(numpy|np|pandas|pd|scipy|pathlib|os|tempfile|collections|typing|argparse|filterpy|rerun|matplotlib|h5py|pooch)([.].*)?"]
      # numpydoc type text such as "(n, 3) array, mm" is split into words: shape symbols and
      # units are not references (our classes are CamelCase; our modules are still checked).
      - ["py:class", "(?!imututorial)[^A-Z].*|[A-Z]|P-1"]
    # Only our own docstrings (BatchedUKF's methods would inherit filterpy's).
    autodoc_inherit_docstrings: false
    # Any cell error fails the build (execute.allow_errors alone only warns).
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    bibtex_reference_style: author_year
    # What chapters write to book/_generated (rerun recordings, tables) is published at the
    # root of the HTML output.
    html_extra_path:
      - book/_generated
    # No intersphinx: its inventories cannot be fetched offline and would fail -W builds.
    suppress_warnings:
      - myst.domains
      # autosummary's :toctree: (which makes it write the module pages) is a toctree inside a
      # page; the pages are put in the navigation by the glob in _toc.yml instead.
      - etoc.toctree

# Jupyter Book 1.x configuration (jupyter-book==1.0.4.post1: builds offline; 2.x downloads its template).
title: "Optimal Stabilization of Periodic Orbits — computed"
author: orbit-companion
copyright: "2026"
exclude_patterns: [_build, .pytest_cache, .venv, "**/.ipynb_checkpoints", "**/README.md", "**/.*.tmp"]
only_build_toc_files: true

execute:
  # the notebooks are executed by `make notebooks` (orbitlib.tools.notebooks) into book/notebooks/, once per change of
  # their inputs, and shared with `make test`; the book renders those executed copies and executes nothing itself
  execute_notebooks: "off"

parse:
  myst_enable_extensions: [amsmath, dollarmath, colon_fence, deflist, substitution]

bibtex_bibfiles:
  - references.bib

latex:
  latex_documents:
    targetname: orbit-companion.tex

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""

repository:
  url: ""

html:
  use_issues_button: false
  use_repository_button: false
  use_edit_page_button: false
  use_multitoc_numbering: true
  extra_footer: "Built offline from executed notebooks; every number is computed by <code>orbitlib</code>."

sphinx:
  local_extensions:
    offline_assets: _ext/
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    - sphinx-mathjax-offline
  config:
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    nb_output_stderr: remove
    nb_merge_streams: true
    mathjax_path: mathjax/tex-chtml.js
    # the book's own figure numbers must not read like the paper's ("Fig. 2"): captions name the paper's figure
    numfig_format: {figure: "Book figure %s"}
    autodoc_member_order: bysource
    autodoc_typehints: none
    autodoc_default_options:
      members: true
      show-inheritance: false
    napoleon_numpy_docstring: true
    napoleon_google_docstring: false
    bibtex_reference_style: author_year
    html_theme_options:
      use_download_button: true
      use_fullscreen_button: false
      launch_buttons: {}
      repository_url: ""
    suppress_warnings: ["mystnb.unknown_mime_type"]
    # types of other packages (no intersphinx: the build is offline)
    nitpick_ignore_regex:
      - [py:class, "numpy\\..*"]
      - [py:class, "np\\..*"]
      - [py:class, "ca\\..*"]
      - [py:class, "casadi\\..*"]
      - [py:class, "pandas\\..*"]
      - [py:class, "scipy\\..*"]
      - [py:class, "matplotlib\\..*"]
      - [py:class, "Path"]
      - [py:class, "Callable"]
      - [py:class, "Fraction"]
      - [py:class, "joblib\\..*"]
      - [py:class, "dask\\..*"]
      - [py:class, "nbclient\\..*"]
      - [py:exc, "nbclient\\..*"]
      - [py:class, "pathlib\\..*"]
      - [py:class, "ctypes\\..*"]
      # numpydoc type words
      - [py:class, "optional|array_like|array-like|callable|iterable|sequence|default.*|path-like|object|type"]
      - [py:class, "(tuple|list|dict|set) of .*"]

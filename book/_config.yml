title: "Reward Estimation via State Prediction: a replication"
author: the rse developers
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints", "figures/**"]
execute:
  # the notebooks are executed by `make book` (papermill) before the build
  execute_notebooks: "off"
html:
  use_issues_button: false
  use_repository_button: false
  home_page_in_navbar: true
launch_buttons:
  notebook_interface: ""
  binderhub_url: ""
  colab_url: ""
  thebe: false
sphinx:
  # MathJax from the book's own _static folder: the pages render math offline
  extra_extensions:
    - sphinx-mathjax-offline
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
  config:
    autodoc_member_order: bysource
    autodoc_preserve_defaults: true
    autodoc_typehints: description
    napoleon_google_docstring: true
    html_show_copyright: true
    html_static_path: [_static]
    html_css_files: [rse.css]
    nb_merge_streams: true
    # markdown outputs (the notebooks' tables) are parsed as MyST, which has tables
    nb_render_markdown_format: myst
    myst_heading_anchors: 3
    html_theme_options:
      use_download_button: false
      search_bar_text: "Search…"

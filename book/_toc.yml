format: jb-book
root: intro
chapters:
  - file: _executed/01_reacher_fixed
  - file: reproducibility

format: jb-book
root: intro
chapters:
  - file: _executed/01_reacher_fixed
  - file: _executed/02_reacher_random
  - file: _executed/03_obstacle
  - file: _executed/04_flappy
  - file: _executed/05_mario
  - file: own_task
  - file: rerunning
  - file: engineering_notes
  - file: api

id: drive-a-square
title: Drive a square
instructions: |
  Drive the simulated Duckiebot around one tile in a square, then write a program in
  square.py that does the same. Run the check when you are done.
pages: [drive, code]
robot: {kind: sim, sharing: per_learner}
check:
  command: [python3, -c, "import pathlib, sys; sys.exit(0 if pathlib.Path('square.py').exists() else 1)"]
  timeout_s: 30
grading: {kind: pass_fail, maximum: 1}

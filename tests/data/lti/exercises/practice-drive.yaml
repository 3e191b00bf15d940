id: practice-drive
title: Drive your own robot (test)
instructions: Drive your practice robot, write my_solution.py in your exercise folder, then run the check.
pages: [drive, code]
robot: {kind: sim, sharing: per_learner}
check:
  command: [python3, -c, "import pathlib; print('checking'); print(0.75 if pathlib.Path('my_solution.py').exists() else 0)"]
  timeout_s: 20
grading: {kind: score_from_output, maximum: 1}

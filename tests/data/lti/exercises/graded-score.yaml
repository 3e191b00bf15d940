id: graded-score
title: A graded exercise (test)
instructions: The check prints the score on its last line.
pages: [drive, code]
robot: {kind: sim, sharing: shared}  # the linked robot, if any: no practice robot per launch
check:
  command: [python3, -c, "print('checking'); print(0.75)"]
  timeout_s: 20
grading: {kind: score_from_output, maximum: 1}

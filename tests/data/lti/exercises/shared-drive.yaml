id: shared-drive
title: Take turns on the lab robot (test)
instructions: Everyone sees the lab robot; one of you drives at a time.
pages: [drive]
robot: {kind: sim, sharing: shared, name: duckiebot}

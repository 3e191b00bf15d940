"""``robot-agent``: placeholder until the robot_agent issue lands."""

import sys


def main() -> int:
    print("robot-agent is not available yet in this version of robot-dashboard "
          "(the robot link, simulator and ROS 2 bridge are being built).", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""ROS message packages kept in the project, and the build of their typesupport."""

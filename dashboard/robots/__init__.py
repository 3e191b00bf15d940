"""The dashboard's side of the robot link: one client per robot agent, and their registry."""

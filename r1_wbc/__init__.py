"""r1_wbc: open whole-body motion control and planning for the Galaxea R1 (core library, no ROS imports)."""

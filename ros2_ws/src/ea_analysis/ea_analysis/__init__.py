"""ROS-free analysis of recorded flights, never flying one: scores, statistics, consistency, the frequency study,
figures, and every generated page (sweep, INDI study, public code) with its --pages-only rebuild."""

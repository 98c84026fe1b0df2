"""Error-state EKF over the ea_model dynamics (ROS-free core in :mod:`ea_estimator.ekf`)."""

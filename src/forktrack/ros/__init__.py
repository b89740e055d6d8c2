"""ROS 1 live integration: the ``kfpos`` node (:mod:`forktrack.ros.node`, needs rospy, i.e. the
system Python with Debian's ROS 1 packages) and its rospy-free processing
(:mod:`forktrack.ros.pipeline`). See docs/ros.md, "Live node"."""

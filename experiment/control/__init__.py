"""The robot's own brain (Sections II–IV and the Appendix): its models, the spline, the Gramian, the task
stack, the controller and the EKF. It never sees the true state."""

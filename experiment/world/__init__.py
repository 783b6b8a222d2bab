"""The simulated truth: the real robot and sensor (control's models plus noise), the scenarios, the plant."""

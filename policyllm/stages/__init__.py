"""Pipeline stages: decision (is the car doing what was asked?), tuner, and the loop."""

"""Host library: talk to an opws positioning board (real or simulated) from the robot computer."""

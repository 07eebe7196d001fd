"""iRobot Roomba 500/600 and Create 2 Open Interface: sans-I/O codec (oi, packets, stream) and driver."""

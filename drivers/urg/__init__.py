"""Hokuyo URG-04LX(-UG01) over SCIP 2.0: sans-I/O codec (scip) and the ranger driver."""

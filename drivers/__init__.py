"""The swappable driver layer: one Driver interface, hardware parts and the lockstep sim client."""

"""Formation science of the seed paper, section 2: the plume/detection model, the binary
coverage of N gas sensors, the placement optimizer and the spacing-law sweep and fit.

Offline science: nothing here runs on a robot. The robot only consumes the fitted law
(`swarmd.law.SpacingLaw`).
"""

"""The swappable driver layer: hardware parts, the lockstep sim client, and their wire codecs.

Importing the package adds its driver kinds ("sim", "hardware") to the core's table
(swarmd.driver.register_kind), so that an agent config naming them can be checked and built.
"""

from drivers import registry as _registry  # noqa: F401  (registers the kinds)

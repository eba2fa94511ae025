"""Names the command line offers as choices, kept free of heavy imports (``impactid --help`` stays fast).

The modules that own these names check against them (tests hold them equal).
"""

ROBOT_NAMES = ("planar3", "panda", "iiwa", "ur5", "ur10")
PRESET_NAMES = ("ideal", "realistic", "realistic-accel", "redundant", "two-contact", "links12", "contact")
"""Built-in scenario sets of the default benchmark, in order."""
ROBOT_PRESETS = ("panda", "iiwa", "ur5", "ur10")
"""Built-in n-DoF scenario sets (``impactid bench --preset panda``)."""
SENSOR_NAMES = ("ideal", "realistic", "realistic-accel", "redundant", "redundant-base")
SCENARIO_NAMES = ("paper", "link1", "link2", "impact", "two-contact", "free", "excitation")
EXECUTORS = ("local", "dask")

"""wmr-control: composite optimal–robust control of a wheeled mobile robot.

Blocks are ``control.NonlinearIOSystem`` objects with named signals; see the
README for how they fit together (the paper's Fig. 5).
"""

from symbolic.wmr_model import WMRVariant
from wmr_control.plant import plant_parameters, wmr_plant

__all__ = ["WMRVariant", "plant_parameters", "wmr_plant"]
__version__ = "0.1.0"

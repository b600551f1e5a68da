"""mucaslam: choose the camera a visual SLAM will track best on.

A cheap network scores every camera's frame for how well ORB-SLAM will track on it; only the best
camera(s) go on to the SLAM. Importing this package has no side effects and imports no heavy
dependency; stages are imported from their own modules (``mucaslam.labels.orb``, ``mucaslam.select.selector``...).
"""

from mucaslam.core.errors import MucaslamError

__version__ = "0.1.0"
__all__ = ["MucaslamError", "__version__"]

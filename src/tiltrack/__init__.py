"""tiltrack: image-based visual tracking control of a wheeled robot with a tilt camera.

The method is Tsai & Song, "Robust Tracking Control of a Mobile Robot with a Tilt Camera".
Equation numbers in docstrings refer to that paper.
"""

__version__ = "0.1.0"

"""stressform: lighter 3D-printable parts that still carry the load."""

__version__ = "0.1.0"

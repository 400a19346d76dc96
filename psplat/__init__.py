"""psplat: end-to-end panoptic Gaussian splatting (PanopticSplatting, Xie et al.).

Importing psplat never touches CUDA; the gsplat backend is imported lazily.
"""

__version__ = "0.1.0"

"""2D pseudo masks for a raw scan: Grounded-SAM (the paper's) or Mask2Former (Panoptic Lifting's).

`python -m psplat.masks <scene> segmenter=grounded_sam|mask2former [vocab=...]` writes
pseudo_semantic/, pseudo_instance/ and classes.json in the layout psplat.data reads.

Modules: `vocab` (class lists), `detection` and `reduction` (the post-processing, pure tensor
functions), `grounded_sam` / `mask2former` (the models, via the optional extra
`pip install 'psplat[masks]'`), `run` (frames, files, resume), `preview`, `cli`.
Nothing here imports transformers at import time.
"""

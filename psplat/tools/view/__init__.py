"""Web viewer of a trained run (viser + nerfview): render modes, objects panel, click to select, edit.

`python -m psplat.tools.view <run folder or checkpoint> [--port 8080]`; needs the `viewer` extra
(`pip install 'psplat[viewer]'`).  Importing this package needs neither viser nor a GPU:
`frames` (what a view shows) and `pick` (which object is under a pixel) are plain torch, shared
with `psplat.tools.render` and the benchmark.
"""

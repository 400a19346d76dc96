"""`python -m psplat.masks <scene> segmenter=...`: see `psplat.masks.cli`."""

from psplat.masks.cli import main

main()

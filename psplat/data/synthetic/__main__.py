"""`python -m psplat.data.synthetic`: see `cli.main`."""

from psplat.data.synthetic.cli import main

main()

# No exposure model (the synthetic room is evenly lit). See psplat/appearance.py.
kind: none

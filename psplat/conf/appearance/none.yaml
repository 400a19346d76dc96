# No exposure model (the synthetic room is evenly lit). See psplat/model/appearance.py.
kind: none

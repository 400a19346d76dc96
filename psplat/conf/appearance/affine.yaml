# Per-training-image affine colour (A_i rgb + b_i) before the photometric loss; off at test
# time and for the labels (psplat/model/appearance.py). For captures with auto-exposure.
kind: affine
lr: 2.0e-2   # Adam; each image is seen only ~max_steps / num_train_frames times
reg: 1.0e-2  # weight of the L2 pull of (A - I, b) to zero

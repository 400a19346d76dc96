# Every loss weight lives here and nowhere else.
# Total = Σ weights[term] · term over the terms the active base and heads produce.
ssim_lambda: 0.2      # L_rgb = (1 - λ) L1 + λ (1 - SSIM)
weights:
  rgb: 1.0            # L_rgb
  sem: 1.0            # L_sem: cross-entropy vs the pseudo semantic map (void ignored)
  ins_dice: 1.0       # L_ins = dice + BCE on Hungarian-matched query masks
  ins_bce: 1.0
  depth: 0.1          # surfel / 2DGS: L1 to the sensor depth on valid pixels (metres)
  normal: 0.05        # surfel / 2DGS: 1 - cos(rendered normal, normal of the rendered depth)
  distortion: 0.1     # 2DGS: depth distortion Σ w_i w_j |z_i - z_j| (metric depth; 10 drove held-out PSNR to ~18 dB in 500 steps)
  warp: 1.0           # L_warp (label warping across adjacent frames, the paper's); 0 = off, see `warp:` below
# Matching cost of the per-frame Hungarian assignment (not a loss weight).
match:
  dice: 1.0
  bce: 1.0
  max_dice_cost: null   # drop matched pairs whose dice cost (1 - dice) is above this; null = keep all (docs/robustness.md)
  co_owner_share: null  # score a matched mask against its query + the unmatched queries with >= this share of their mass inside it (merged masks); null = off
# Pseudo labels near their own mask's boundaries count less in L_sem and L_ins: weight ramps from
# min_weight at a boundary to 1 at radius_px pixels from it (psplat/losses/edge_weights.py).
edge_weight:
  radius_px: null       # null = off (every labelled pixel weight 1)
  min_weight: 0.2
# Label warping (used when weights.warp > 0): a step also renders the warped head's labels of one
# adjacent training frame n (picked among `offsets`, in positions of the training list; its
# geometry fixed) and compares them with this view's own render at the warped pixels (docs/ablations.md).
warp:
  offsets: [-2, -1, 1, 2]
  depth: sensor_then_rendered   # sensor | rendered | sensor_then_rendered (sensor where valid)
  occlusion_tol: 0.05           # drop pixels whose depth in n disagrees by > tol*z; null = off (the paper)
  distance: l1                  # l1 | l2
  head: semantic                # the head whose channels are warped (its key, == head.parts.<key>)
  logp_map: semantic_logp       # that head's map of per-pixel log-probabilities [H, W, C]
  start_step: 0                 # the term's first step
  every: 1                      # render the neighbour every n-th step (1: every step; docs/ablations.md for the cost)
  scale: 1.0                    # the neighbour's label render at this fraction of the resolution

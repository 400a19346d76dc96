# Every loss weight lives here and nowhere else.
# Total = Σ weights[term] · term over the terms the active base and heads produce.
ssim_lambda: 0.2      # L_rgb = (1 - λ) L1 + λ (1 - SSIM)
weights:
  rgb: 1.0            # L_rgb
  sem: 1.0            # L_sem: cross-entropy vs the pseudo semantic map (void ignored)
  ins_dice: 1.0       # L_ins = dice + BCE on Hungarian-matched query masks
  ins_bce: 1.0
# Matching cost of the per-frame Hungarian assignment (not a loss weight).
match:
  dice: 1.0
  bce: 1.0

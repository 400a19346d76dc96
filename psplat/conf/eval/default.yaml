# Evaluation after training (psplat.eval.EvalConfig reads exactly these keys).
fusion: query_class      # query_class (one thing class per query, voted in 3D) | pixel (per-pixel argmax, the paper's words)
robust_threshold: 0.005  # PQ ignores classes under this pixel fraction in prediction or GT (0 keeps all)
panel_frames: 2          # first held-out frames drawn next to the ground truth (panels/)
protocol: heldout        # heldout: the test split (the paper's) | all: every frame (a fitting check)
min_segment_frac: 0.001  # thing segments under this share of the scored pixels -> void (docs/robustness.md); 0 = off
merge_split_queries: null  # the older rule, only with gaussian_grouping=null (0.7 then): same-class queries sharing training pseudo segments in > this share of frames -> one segment; null = off
mixed_query_share: 0.25  # query_class fusion: queries whose 2nd thing class has >= this share of their pixels keep per-pixel classes (docs/robustness.md); null = off
gaussian_grouping: 0.92  # split / join queries by their Gaussians' training pseudo segments: one object iff together in > this share of co-seen frames (docs/robustness.md); replaces merge_split_queries; null = off
grouping_edge_px: 2  # the grouping reads pseudo segments only where no other segment lies within this many pixels (rims off by a few pixels); 0 = everywhere
grouping_join: 0.9  # pieces of one class from different queries sharing a segment in > this share of frames are joined; null = gaussian_grouping's value
grouping_small_object_affinity: null  # a cluster under 10 % of its query whose mean co-membership with each big cluster is below this is an object of its own (a box a query shares with a chair); null = it joins the big cluster it agrees with most
panopticrecon_variant: scannet  # test/panopticrecon/* keys (the paper's Table I protocol): scannet (TP at IoU > 0.1) | scannetpp (> 0.3); docs/metrics.md

# Repair of the training pseudo masks from the other views, before training (psplat/mask_repair,
# docs/data.md). Every data layout gets it; each check needs sensor depth (skipped, and logged,
# without). null switches a check off; mask_repair=none switches all off.
depth_tol: 0.1                # pseudo-mask pixels off their segment's local depth by > this (relative) -> void
depth_window: 21              # ... the box (pixels, odd) of that local depth
segment_vote: 16              # thing instances / per-frame stuff classes the other views contradict take the class they vote for, from this many neighbour views
segment_vote_own_share: 0.25  # ... when at most this share of the votes of its kind are for its own class
segment_vote_new_share: 0.5   # ... and at least this share for the new one
segment_split: 32             # thing segments the other views hold apart (two touching objects merged by the segmenter) are split, from this many neighbour views
segment_split_threshold: 0.9  # ... the share rule (when the key below is null): parts together in more than this share of their views stay one object
segment_split_min_apart_views: 2  # ... parts that fewer than this many views hold apart (draw a line between) stay one object; null = the share rule above
view_vote: null               # every training pixel -> its majority label over this many neighbour views that see its 3D point
vote_depth_tol: 0.03          # a neighbour view votes where its depth agrees with the point's within this (relative)

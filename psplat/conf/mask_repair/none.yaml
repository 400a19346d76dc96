# No repair: the pseudo masks train as read (every check of default.yaml switched off).
defaults:
  - default
  - _self_
depth_tol: null
segment_vote: null
segment_split: null
view_vote: null

# @package base.densify
# No densification: the initial Gaussians are optimised as they are (no _target_: no densifier).
enabled: false

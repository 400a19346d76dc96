# @package base.densify
# No densification: the initial Gaussians are optimised as they are.
enabled: false

# The paper's heads: semantic (label or feature blending) and query-guided instances.
# The options below are the command-line surface (head.blend=feature, head.attention=global, ...);
# `parts` composes the two heads from them (each a Hydra _target_, called with scene= and seed=).
name: panoptic
blend: label            # label (LB, the paper's) | feature (FB, the ablation)
attention: local        # local (view frustum only) | global (all Gaussians)
num_queries: auto       # auto: 1.2 x the instances estimated from the pseudo masks (docs/data.md) | an integer
semantic_dim: 16
semantic_hidden: 64
instance_dim: 32
temperature: 0.1        # softmax over queries of A/τ; see docs/instance_temperature.md
query_init: masks       # masks (k-means of back-projected pseudo-mask centres) | points (FPS over the Gaussians); docs/instance_queries.md
query_sigma: null       # initial query σ in metres; null = 0.75 x (scene volume / N)^(1/3)
query_max_sigma_ratio: null  # bound on each query σ axis, x its initial σ; null = unbounded (as in the paper); docs/instance_queries.md
class_prior_power: 0.1  # predicted class = argmax(log p - this x log(pseudo-mask class share)): thin / small classes keep their pixels under noisy masks; 0 = plain argmax (psplat/heads/class_prior.py, docs/robustness.md)
label_filter_px: 6      # predicted class / object probabilities guided-filtered by the RGB render (radius, px): boundaries snap to the image's edges; null = off (psplat/heads/label_filter.py, docs/robustness.md)
label_filter_eps: 1.0e-4  # the filter's ridge weight (colour units^2): smaller follows colour edges more closely
semantic_feature_lr: 5.0e-3
semantic_lr: 1.0e-3
instance_feature_lr: 5.0e-3
query_lr: 5.0e-3
parts:
  semantic:
    _target_: psplat.heads.panoptic.semantic_head
    blend: ${...blend}
    feature_dim: ${...semantic_dim}
    hidden_dim: ${...semantic_hidden}
    feature_lr: ${...semantic_feature_lr}
    lr: ${...semantic_lr}
    edge_radius_px: ${loss.edge_weight.radius_px}   # pixel weights near pseudo boundaries live in conf/loss
    edge_min_weight: ${loss.edge_weight.min_weight}
    prior_power: ${...class_prior_power}
    filter_radius_px: ${...label_filter_px}
    filter_eps: ${...label_filter_eps}
  instance:
    _target_: psplat.heads.panoptic.instance_head
    num_queries: ${...num_queries}
    feature_dim: ${...instance_dim}
    temperature: ${...temperature}
    attention: ${...attention}
    feature_lr: ${...instance_feature_lr}
    lr: ${...query_lr}
    query_sigma: ${...query_sigma}
    query_max_sigma_ratio: ${...query_max_sigma_ratio}
    query_init: ${...query_init}
    match_dice: ${loss.match.dice}   # the Hungarian matching cost's weights live in conf/loss
    match_bce: ${loss.match.bce}
    match_max_dice_cost: ${loss.match.max_dice_cost}
    match_co_owner_share: ${loss.match.co_owner_share}
    edge_radius_px: ${loss.edge_weight.radius_px}
    edge_min_weight: ${loss.edge_weight.min_weight}
    filter_radius_px: ${...label_filter_px}
    filter_eps: ${...label_filter_eps}

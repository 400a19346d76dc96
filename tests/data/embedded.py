"""The config of a small embedded scene at twice the default noise, composed from conf/
as train.py does: what the mask checks' end-to-end tests load through load_scene_from_config."""

from pathlib import Path

CONF = Path(__file__).resolve().parents[2] / "conf"


def noisy_embedded_data_config(tmp_path, width: int, height: int, frames: int, *overrides: str):
    """-> the composed config (a DictConfig) of a width x height, `frames`-frame generated room at
    noise_scale 2, cached under tmp_path, with further overrides."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[
            f"data.synthetic.width={width}", f"data.synthetic.height={height}",
            f"data.synthetic.num_frames={frames}", "data.synthetic.noise_scale=2",
            f"data.cache_dir={tmp_path / 'scene_cache'}", *overrides])
    return cfg

"""MJCF plant models shipped with hybridpg_mj (installed as ``hybridpg_mj.models``)."""

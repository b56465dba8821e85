"""Variant records (one TOML file per row of the paper's Table 1); installed as ``ninet.variants``."""

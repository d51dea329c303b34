"""lerobot policy plugins shipped with bimanual (registered with lerobot's ``PreTrainedConfig``)."""

"""ACT with a left/right arm speed-synchronisation loss (``--policy.type=act_sync``)."""

from bimanual.policies.act_sync.configuration_act_sync import ACTSyncConfig

__all__ = ["ACTSyncConfig"]

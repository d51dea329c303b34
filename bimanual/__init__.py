"""bimanual: record, train, evaluate and report imitation-learning policies on sim_tasks dual-arm tasks."""

__version__ = "0.1.0"

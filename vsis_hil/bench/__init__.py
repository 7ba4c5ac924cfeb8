"""The bench: the closed loop over the bus in three time modes, the paper's task, metrics, figures."""

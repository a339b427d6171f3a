"""pbn_safety: the pose gate, the safety supervisor (tracker loss, hung nodes, halt/resume) and its node."""

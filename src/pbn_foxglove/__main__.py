"""`python -m pbn_foxglove`: the bridge node (pbn_foxglove.node)."""

from .node import main

main()

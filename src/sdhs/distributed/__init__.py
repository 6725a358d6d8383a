"""The distributed HIL: the units as processes over UDP, the supervisor, links, faults and safety (docs/distributed.md)."""

"""A Zenoh router as a skillshot service (the local stand-in for the eclipse/zenoh image)."""

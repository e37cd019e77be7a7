"""``skillshot improve``: the whole autonomous-improvement experiment, end to end, resumable."""

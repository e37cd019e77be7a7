"""The policy server: the task policy behind the bus."""

"""The sim service: one MuJoCo robot per process, on the bus."""

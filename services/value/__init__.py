"""The value critic: V(o_t, a_{t:t+H-1}) behind the bus."""

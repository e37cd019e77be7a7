"""Serving learned models on the bus: micro-batching, hot reload, and clients with the models' interface."""

"""Algorithms as losses: ``loss(model, params, batch, cfg) -> (loss, metrics)``."""

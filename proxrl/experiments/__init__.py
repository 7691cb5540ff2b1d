"""Experiments: the paper reproduction and studies, built on resumable run sets."""

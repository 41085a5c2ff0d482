"""Dynamics learned from a dataset alone (the `learned` scorer's model): config, data,
training, a pickle-free file format and held-out measurements. ``vdiff.models.dynamics``
holds the network."""

from vdiff.dynamics.io import load_dynamics, read_dynamics_meta, save_dynamics

__all__ = ["load_dynamics", "read_dynamics_meta", "save_dynamics"]

"""Maze2D datasets: generation (``generate``), files (``io``, ``minari``), normalizers,
horizon windows (``windows``) and the LightningDataModule (``datamodule``).

Import the submodules directly; this package imports nothing, so ``vdiff.data.normalizers``
(used by planning) does not pull in h5py or Lightning.
"""

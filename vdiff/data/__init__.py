"""Maze2D datasets: generation (``generate``), files (``io`` loads any format; ``hdf5`` ours
and D4RL's layout, ``minari`` Minari's, ``paths`` where they live), normalizers, horizon
windows (``windows``) and the LightningDataModule (``datamodule``).

Import the submodules directly; this package imports nothing, so ``vdiff.data.normalizers``
(used by planning) does not pull in h5py or Lightning.
"""

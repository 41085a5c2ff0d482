"""Hyper-parameter studies on Optuna's RDB storage: ``horizon`` (the halved-horizon study),
run as ``vdiff sweep ...`` or ``python sweeps/horizon.py ...``; what they need from training
(the model cache, pruning) is ``vdiff.training.sweep``."""

"""Lightning wiring: the system, callbacks, checkpoints and the ``train(cfg)`` entry point."""

"""The run around the step: the host loop (``runner``), the run directory and its lock
(``run_dir``), metric rows and TensorBoard (``metric_log``, ``metrics_file``), Orbax checkpoints
(``checkpoint``), memory checks and timing shared with benchmarks/ (``host``), and output paths
(``paths``)."""

"""The experiment runner: ``scripts/run_experiment.py`` and ``ilc_run_experiment``.

``cli`` (entry point) → ``options`` (the typed flags), ``params`` (the parameter file),
``domain`` (a private ROS graph), ``supervisor`` (start, watch, stop the node
processes), ``progress`` (the lines it prints); ``registry`` lists the executables.
Nothing here is imported by this file, so ``registry`` stays importable on its own.
"""

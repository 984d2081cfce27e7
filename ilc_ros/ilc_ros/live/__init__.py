"""The live view: a Foxglove WebSocket server fed from the graph, and run playback.

``feed`` turns the graph's messages (CDR, as they travel) into the channels a Foxglove
layout plots: the raw samples and efforts, q_d and the tracking error at the samples'
stamps, the per-trial figures, the trial events and the arm's transforms. The live-view
node feeds it from the running graph, ``scripts/view_run.py`` from a run's bags.
"""

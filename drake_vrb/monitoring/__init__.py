"""What a run shows and keeps: clearances and collision counts, the Meshcat visualizer and its
replay, the plots, and the log of a run."""

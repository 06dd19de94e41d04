"""flowdir: which way things move and how fast, from a displacement or from optical flow."""

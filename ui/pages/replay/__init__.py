"""The Replay page: preview a generated path, run it on the twin or the arms, measure it."""

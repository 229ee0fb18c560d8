"""Work that runs off the GUI thread: rendering, training, recording, replays, tasks."""

"""`swarm sitl`: the whole swarm as real processes on 127.0.0.1 (the project's main job)."""

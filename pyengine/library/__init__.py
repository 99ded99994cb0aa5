"""The motion library: takes into a `database.Database`, the `graph.MotionGraph` built from it
(`distributed` for a cluster's share of the search), its `quality` report, and the embedded
default `data`. Below the engine; above `pyengine.music` (a take's tempo from its audio)."""

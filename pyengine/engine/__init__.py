"""The virtual dancers: the `engine.Engine` walking a graph in real time (its `Paced` loop), the
`ensemble` of several, the mode plugin registry (`modes`) and the performer's `gestures`.
Above the library and the music; below the show."""

"""The music heard: the beat `clock` sources and their spec parser, and the `audio` they
track (WAV files, a sound card). Imports only the bottom of the package."""

"""The live show: the engine in real time with its performer source, publishing and control.

`server` runs it (`Show`, the engine side); `remote` attaches to it from another process or
machine (`RemoteEngine`); `wire` and `control` are the two message kinds between them, and
`addresses` the endpoints they share, `codec` the msgpack form both are derived with; `keys`
the CURVE keys, `channel` the control channel's socket; `config` reads the stage setup file
and `outputs` sends every tick to the stage's own tools (OSC, VMC, NatNet, PosiStageNet).
Importing this package imports none of them, so a remote frontend pulls in only the client
side.
"""

"""The live show: the engine in real time with its performer source, publishing and control.

`server` runs it (`Show`, the engine side); `remote` attaches to it from another process or
machine (`RemoteEngine`); `wire` and `control` are the two message kinds between them, and
`addresses` the endpoints they share; `config` reads the stage setup file. Importing this
package imports none of them, so a remote frontend pulls in only the client side.
"""

"""The remote console (the paper's remote consulting, Fig. 7).

`protocol` parses and bounds what a page sends; `access` decides who may connect and act
(a token beyond loopback, one operator at a time, a rate limit); `operator` carries the
commands out on the controller in the loop (the emergency stop, pause, set points and gains).
The server and the page that use them are not built yet.
"""

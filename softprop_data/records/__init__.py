"""The record types every floor shares, importing nothing above ``errors``.

``messages``: the timestamped messages a source yields, before synchronisation (capture side).
``dataset``: the plain records that go into a softprop file and come back out of it (format side).
"""

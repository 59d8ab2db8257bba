"""Imported first by the starter process alone (``services/starter.py``'s ``PRELOAD``), never by
a service: it puts the starter in a session of its own, as the services are.

Spawned by the launcher, the starter is in the launcher's process group, where a signal meant
for the launcher's group lands too: a terminal's hangup, ``kill -- -PGID``, ``timeout``'s
SIGTERM. Killed so, it would take every service with it at once (a service stops when its
parent goes), where the launcher stops them in order, the plant first and the recorder last.
"""

import os

if os.getpid() != os.getpgid(0):  # not a group leader already: setsid would fail
    os.setsid()

"""The project's LCM message types, generated from ``schemas/lcm/*.lcm``.

``softprop_data.lcmtypes.softprop`` is generated code: do not edit it. After changing a
definition, regenerate it from the repository root with::

    .venv/bin/lcm-gen -p --ppath softprop_data/lcmtypes schemas/lcm/*.lcm

A test checks that the committed files equal what ``lcm-gen`` writes.
"""

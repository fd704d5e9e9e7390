"""Write a rig recording as a real rig would have recorded it, with a ``mapping.toml`` beside it.

``export_recording`` (``folder``) writes one recording per session in the chosen format (the
exporters: ``_raw``, ``_ros``, ``_lcm`` over ``_common``) and the mapping that says what every
topic means (``_mapping``).
"""

from __future__ import annotations

from softprop_data.simulate.export._lcm import lcm_channel
from softprop_data.simulate.export._mapping import MAPPING_FILE, ExportFormat
from softprop_data.simulate.export.folder import export_recording

__all__ = ["MAPPING_FILE", "ExportFormat", "export_recording", "lcm_channel"]

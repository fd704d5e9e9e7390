"""Import open3d lazily (it costs about a second), preloading libusb where the system lacks it.

open3d-cpu links ``libusb-1.0.so.0``. Debian's libusb-1.0-0 provides it; where it is missing,
the copy inside the ``libusb-package`` wheel is loaded first with ctypes so the import succeeds.
"""

from __future__ import annotations

import ctypes
import functools
from types import ModuleType

from softprop_data.errors import SoftPropError

__all__ = ["open3d"]


def _preload_libusb() -> None:
    try:
        ctypes.CDLL("libusb-1.0.so.0", mode=ctypes.RTLD_GLOBAL)
        return
    except OSError:
        pass
    try:
        import libusb_package

        library = libusb_package.get_library_path()
    except Exception:  # the package is optional; the import error below says what to do
        return
    if library is not None:
        ctypes.CDLL(str(library), mode=ctypes.RTLD_GLOBAL)


@functools.cache
def open3d() -> ModuleType:
    """The open3d module, imported on first use."""
    _preload_libusb()
    try:
        import open3d as o3d
    except ImportError as error:
        raise SoftPropError(
            f"open3d cannot be imported ({error}); install open3d-cpu and libusb-1.0 "
            "(Debian: apt-get install libusb-1.0-0)"
        ) from error
    return o3d

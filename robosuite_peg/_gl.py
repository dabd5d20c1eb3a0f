"""Headless OpenGL backend selection, done before MuJoCo or robosuite is imported.

Unless ``MUJOCO_GL`` is set, EGL is used when an EGL display can be initialised, else OSMesa when
its library loads. ``PYOPENGL_PLATFORM`` follows. If neither works, ``MUJOCO_GL`` is left unset and
:func:`select_backend` returns ``None`` (``robosuite_peg.GL_BACKEND``): install Debian's ``libegl1
libegl-mesa0 libgl1-mesa-dri`` (or ``libosmesa6``), e.g. with ``make setup``, or set ``MUJOCO_GL`` to a
backend that works here.

Unless ``LP_NUM_THREADS`` is set, it is set to ``0``: Mesa's software rasteriser (llvmpipe) then
draws in the calling thread. Its default worker threads keep running after ``mjr_render`` returns
and compete with the simulation for the cores; on a 2-core machine that made a camera step cost
4.5 ms instead of 2 ms for our 128x128 frames (``benchmarks/env_speed.py``). Hardware GL ignores it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os


def _egl_works() -> bool:
    """Whether an EGL device display initialises (the way MuJoCo's EGL context opens one)."""
    try:
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
    except OSError:
        return False
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    get_display = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query or not get_display:
        return False
    query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                                     ctypes.POINTER(ctypes.c_int))(query)
    platform_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(get_display)
    devices = (ctypes.c_void_p * 8)()
    count = ctypes.c_int()
    if not query_devices(8, devices, ctypes.byref(count)):
        return False
    egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    egl.eglTerminate.argtypes = [ctypes.c_void_p]
    for i in range(count.value):
        display = platform_display(0x313F, devices[i], None)  # EGL_PLATFORM_DEVICE_EXT
        major, minor = ctypes.c_int(), ctypes.c_int()
        if display and egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
            egl.eglTerminate(display)
            return True
    return False


def _osmesa_works() -> bool:
    try:
        ctypes.CDLL(ctypes.util.find_library("OSMesa") or "libOSMesa.so.8")
        return True
    except OSError:
        return False


def select_backend() -> str | None:
    """Pick and export the GL backend (see the module docstring); returns it, or None."""
    os.environ.setdefault("LP_NUM_THREADS", "0")  # before any GL library initialises (module docstring)
    if os.environ.get("MUJOCO_GL"):
        chosen = os.environ["MUJOCO_GL"].lower()
    elif _egl_works():
        chosen = "egl"
    elif _osmesa_works():
        chosen = "osmesa"
    else:
        return None  # neither works (module docstring)
    os.environ["MUJOCO_GL"] = chosen
    if chosen in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen

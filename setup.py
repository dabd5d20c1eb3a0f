"""Shim for tools that still call ``setup.py``: all metadata, the version and the dependencies are in pyproject.toml."""

from setuptools import setup

setup()

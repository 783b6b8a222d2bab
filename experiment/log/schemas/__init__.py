"""Verbatim JSON schemas of the Foxglove well-known message types that navstudy logs use.

This directory is a package only so that setuptools ships the ``*.json`` files as package data
(pyproject's ``[tool.setuptools.package-data] "*" = ["*.json", ...]``); ``experiment.log.format``
loads them with ``importlib.resources``. See README.md here for where each file comes from.
"""

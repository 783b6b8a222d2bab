"""The offline player's page, script and style (package data, read with importlib.resources)."""

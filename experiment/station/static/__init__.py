"""The station's pages, scripts and style sheet (package data)."""

"""Widgets the pages share: plots, the scene view, banners and the status bar."""

"""The app's pages, one folder each: what a page shows and the panels it is built from."""

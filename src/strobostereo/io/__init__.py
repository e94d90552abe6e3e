"""File formats and crash-safe writes: atomic files, images, the run store, X3P/CSV/PLY."""

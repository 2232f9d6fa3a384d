"""One mobile robot of the fleet (or several hosted in one process)."""

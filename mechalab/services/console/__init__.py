"""The operator console: the ``lab`` CLI, fleet launcher, tasks, storage and reports."""

"""The lab's services; each is a package with an I/O-free core and a thin ``node`` module."""

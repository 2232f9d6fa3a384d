"""The link between the high-level and the low-level controller: RS232 (pty) or cc2500 radio."""

"""Processes: the node graph and how it is started (launch descriptions, the one-host DDS
profile, the engines that run a sweep's workers) and stopped (Ctrl-C, SIGTERM)."""

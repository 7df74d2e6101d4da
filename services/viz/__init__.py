"""Visualisation adapters: Rerun logging and matplotlib figures. Algorithms never import these."""

"""The perception service: scan + pose -> tracked obstacles, dynamic areas, observed cells (Sec. 7.2.1)."""

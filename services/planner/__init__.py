"""The planner service: high-level goals (Sec. 7.1) and low-level FMM paths (Sec. 7.2.2)."""

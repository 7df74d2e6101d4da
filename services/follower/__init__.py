"""The follower service: path + pose + scan returns -> velocity commands (Sec. 7.2.3)."""

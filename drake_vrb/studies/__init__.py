"""Studies of many runs: sweep files, their runs on Ray, and the result table."""

"""Real robots as LeRobot plugins."""

"""Files in and out: scenario, airframe, mission and obstacle files, flight logs, trajectory tables."""

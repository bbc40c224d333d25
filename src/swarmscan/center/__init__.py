"""Control center: flies N drones at once from mission.json, safety monitor, frame store."""

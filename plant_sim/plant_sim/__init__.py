"""plant_sim."""

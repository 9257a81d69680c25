"""legdrop_sim: the leg model, sensor models and nodes that stand in for the bench."""

"""The MLP family: configuration, training (modeling) and numpy inference."""

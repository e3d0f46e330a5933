"""The LSTM family: configuration, training (modeling) and numpy inference."""

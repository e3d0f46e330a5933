"""The SVM family: configuration, training (modeling) and numpy inference."""

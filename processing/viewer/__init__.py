"""``forcekit view``: processed sequences, datasets and submissions in the browser."""

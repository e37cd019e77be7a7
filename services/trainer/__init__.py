"""The trainer: trains or fine-tunes policy, skills and value model on merged datasets; announces checkpoints."""

"""Self-supervised finetuning of the pre-detector on a new domain (thesis 4.3, 5.7)."""

"""The Training page: one-click retraining and what the models learned."""

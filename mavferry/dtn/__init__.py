"""The delay-tolerant network model: traffic, the ferry environment, AD metrics."""

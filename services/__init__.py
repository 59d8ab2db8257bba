"""Thin services wrapping the pure core with Zenoh and MCAP: one OS process each."""

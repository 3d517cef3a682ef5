"""Tests of the exploration algorithms (agents/exploration)."""

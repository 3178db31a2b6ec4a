"""Shared types, errors, frames and clocks: the vocabulary every layer speaks."""

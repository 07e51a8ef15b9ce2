"""The shipped study files (YAML), installed as package data."""

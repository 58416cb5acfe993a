"""The built-in environments with Gymnasium's API (part 1 of the bbk-py issue)."""

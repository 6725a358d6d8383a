"""The loops, closed in-process: the ideal (full-digital) loop and the HIL loop, their result and summary."""

"""The Sessions page: the table of recorded sessions, one session's curves and the annotation
form."""

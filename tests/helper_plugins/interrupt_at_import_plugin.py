"""A test plugin module that raises KeyboardInterrupt while it is imported; discovery must
list it as broken and go on (a real Ctrl-C still stops the program)."""

raise KeyboardInterrupt

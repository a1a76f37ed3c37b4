"""The ``dojo`` subcommands, one module each: parse the flags, call a service, print. No
command module imports another."""

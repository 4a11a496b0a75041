"""Format modules, one per file format; each defines a module-level ``FORMAT``
(:class:`dbbkit.log.logformat.LogFormat`).

Importing this package imports no format: the registry's static table
(:data:`dbbkit.log.registry.BUILTIN`) names the modules and their sniffing order, and
loads them on first use.
"""

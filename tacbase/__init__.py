"""The toolkit's base layer: torch-free helpers every stage uses and no stage re-implements.

- :mod:`tacbase.errors`: the root error class and the exit codes every command line shares;
- :mod:`tacbase.atomic_output`: atomic files and whole-directory outputs that never leave half a set behind;
- :mod:`tacbase.cli_runner`: the one way a ``python -m <package>`` entry parses, runs and reports errors;
- :mod:`tacbase.progress`: progress bars that switch themselves off when nobody is watching;
- :mod:`tacbase.markdown_table`: the markdown tables the reports print.

It imports nothing from the other packages (it is the bottom of the stage graph).
"""

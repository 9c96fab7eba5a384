"""A teach session: the program file, the session loop, the significant poses (program.json)."""

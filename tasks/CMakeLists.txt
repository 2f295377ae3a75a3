# drystone_tasks: no code yet (see README.md for what this module will hold).

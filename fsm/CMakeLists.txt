# drystone_fsm: no code yet (see README.md for what this module will hold).

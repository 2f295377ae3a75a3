# firmware_like: see below

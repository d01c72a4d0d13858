"""Stage 2: area division (report chapter 3). See darp.py for the algorithm."""

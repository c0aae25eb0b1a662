"""RABBIT hybrid model, HZD outputs, IO controller and hybrid simulator."""

"""Control: the controller contract implementations (CTC, PD + gravity) and gain schedulers."""

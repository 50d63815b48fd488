"""`python -m sim_plant`: the plant process (sim_plant/plant.py)."""

from sim_plant.plant import main

if __name__ == "__main__":
    raise SystemExit(main())

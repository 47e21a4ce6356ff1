"""The plant: signal chain, MuJoCo model, the twin (batched) and the twin behind the DAQ seam."""

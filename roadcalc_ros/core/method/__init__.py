"""The method: step 1 (system A guided), step 2, system AB, the sensor estimator."""

class ThermalInputError(ValueError):
    """Bad input to the thermal model: the message names the quantity, the value and the range."""

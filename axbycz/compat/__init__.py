"""Drop-in front ends with other libraries' argument names (axbycz.compat.opencv)."""

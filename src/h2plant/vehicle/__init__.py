"""The A6 car: five-link corners, tyres, chassis, 4-poster and road rigs, reference-car parts."""

from .car import CarModel, car
from .data import CORNERS, load_car_data

__all__ = ["car", "CarModel", "load_car_data", "CORNERS"]

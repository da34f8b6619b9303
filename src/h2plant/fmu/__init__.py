"""FMI 2.0 export: the variable table, modelDescription.xml, generated glue C and packaging."""

from .spec import PlantSpec

__all__ = ["PlantSpec"]

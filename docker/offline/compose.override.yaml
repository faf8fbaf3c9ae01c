# docker/compose.yaml on the base images of build-base-images.sh (no registry needed):
#   docker compose -f docker/compose.yaml -f docker/offline/compose.override.yaml up --build
services:
  db:
    image: topomerge-offline/postgres:15
  api1:
    build:
      args:
        PYTHON_IMAGE: topomerge-offline/python:3.11
  worker1:
    build:
      args:
        PYTHON_IMAGE: topomerge-offline/python:3.11
  api2:
    build:
      args:
        PYTHON_IMAGE: topomerge-offline/python:3.11
  worker2:
    build:
      args:
        PYTHON_IMAGE: topomerge-offline/python:3.11

# occrisk service image: docker build -t occrisk . && docker run -p 8000:8000 occrisk
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /app

COPY client/ client/
COPY pyproject.toml README.md ./
COPY service/ service/
RUN pip install ./client . && useradd --create-home occrisk

USER occrisk
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=3s CMD python -c "import urllib.request,sys; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz').status != 200)"
CMD ["uvicorn", "occrisk_service.api.app:create_app", "--factory", "--host", "0.0.0.0", "--port", "8000"]

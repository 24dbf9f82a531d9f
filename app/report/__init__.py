"""The session report of a clinic visit: data (data.py), figures (figures.py, matplotlib),
a PDF (pdf.py, fpdf2) and a print-friendly HTML page (html.py)."""

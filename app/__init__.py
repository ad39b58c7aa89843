"""The r2r2r browser authoring app (Viser). A front end over ``pipeline``; it computes nothing itself."""

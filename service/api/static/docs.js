// Swagger UI over this service's OpenAPI document, from the files the service serves itself
// (/ui/vendor/, out of an installed package): it works on a machine with no internet.
window.ui = SwaggerUIBundle({
  url: "/openapi.json",
  dom_id: "#swagger-ui",
  deepLinking: true,
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
  layout: "BaseLayout",
});

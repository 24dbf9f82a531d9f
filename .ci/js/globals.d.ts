// The one global the pages load with a classic <script>: uPlot (static/vendor/uPlot).
declare const uPlot: any;

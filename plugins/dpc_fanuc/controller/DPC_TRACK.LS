/PROG  DPC_TRACK
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "dpc stationary tracking";
PROG_SIZE	= 0;
CREATE		= DATE 24-01-01  TIME 00:00:00;
MODIFIED	= DATE 24-01-01  TIME 00:00:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 12;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !UNTESTED ON A CONTROLLER ;
   2:  !stationary tracking at PR[81] ;
   3:  !back off along tool -Z (PR[84]) ;
   4:  !a zero-distance tracking move ;
   5:  !would raise DPMO-005 ;
   6:  L PR[81:DPC target] 100mm/sec FINE Tool_Offset,PR[84:DPC backoff]    ;
   7:  Track DPM[1] ;
   8:  !arrival: DO[1] on, DPM offsets ;
   9:  !applied until the sync input ;
  10:  L PR[81:DPC target] 20mm/sec FINE DB 0.0mm,DO[1:DPC tracking]=ON    ;
  11:  Track End ;
  12:  DO[1:DPC tracking]=OFF ;
/POS
/END
